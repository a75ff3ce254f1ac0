// Validates QIF documents against the QIF 3.0 schemas with the JDK's own validator
// (javax.xml.validation: Xerces, which checks QIF's xs:key/xs:keyref identity constraints;
// Python's xmlschema reports false keyref errors on valid samples and lxml cannot load the set).
// Usage: java QifValidate.java SCHEMA_DIR FILE... (SCHEMA_DIR/QIFDocument.xsd without the remote
// xmldsig import, which cannot be fetched offline and no QIF type needs). Prints "FILE: valid"
// or "FILE:LINE:COLUMN: message" per error; exits 1 if any file is invalid.
import java.io.File;
import javax.xml.XMLConstants;
import javax.xml.transform.stream.StreamSource;
import javax.xml.validation.Schema;
import javax.xml.validation.SchemaFactory;
import javax.xml.validation.Validator;
import org.xml.sax.ErrorHandler;
import org.xml.sax.SAXParseException;

public class QifValidate {
    public static void main(String[] args) throws Exception {
        SchemaFactory factory = SchemaFactory.newInstance(XMLConstants.W3C_XML_SCHEMA_NS_URI);
        Schema schema = factory.newSchema(new File(args[0], "QIFDocument.xsd"));
        boolean allValid = true;
        for (int k = 1; k < args.length; k++) {
            final String name = args[k];
            final int[] errors = {0};
            Validator v = schema.newValidator();
            v.setErrorHandler(new ErrorHandler() {
                public void warning(SAXParseException e) {}
                public void error(SAXParseException e) { report(e); }
                public void fatalError(SAXParseException e) { report(e); }
                private void report(SAXParseException e) {
                    errors[0]++;
                    System.out.println(name + ":" + e.getLineNumber() + ":" + e.getColumnNumber() + ": " + e.getMessage());
                }
            });
            try {
                v.validate(new StreamSource(new File(name)));
            } catch (SAXParseException e) {
                // already reported through the handler
            }
            if (errors[0] == 0) System.out.println(name + ": valid");
            allValid &= errors[0] == 0;
        }
        System.exit(allValid ? 0 : 1);
    }
}
